// The review page in headless Chromium, as a map engineer uses it. Run by
// tests/web/review_page_test.cpp against a live hdmapd (a simulated base map and a processed
// drive); exits non-zero with the failed expectation. Environment:
//   HDMAP_URL, HDMAP_ENGINEER_TOKEN, HDMAP_READER_TOKEN, HDMAP_REGIONS (how many regions the map
//   has), HDMAP_JOB (the drive's job id), HDMAP_COMMENT (the review comment to write),
//   HDMAP_SCREENSHOTS (a directory for review-page.png and review-jobs.png, optional), CHROMIUM
//   (default /usr/bin/chromium).
import { chromium } from 'playwright-core';

const env = (k, d) => {
  const v = process.env[k] ?? d;
  if (v === undefined) throw new Error(`missing environment variable ${k}`);
  return v;
};
const url = env('HDMAP_URL');
const regions = Number(env('HDMAP_REGIONS'));
const jobId = env('HDMAP_JOB');
const comment = env('HDMAP_COMMENT');
let step = 'start';
const expect = (cond, what) => {
  if (!cond) throw new Error(`${step}: expected ${what}`);
};
const log = (...a) => console.log(`[${step}]`, ...a);

const browser = await chromium.launch({ executablePath: env('CHROMIUM', '/usr/bin/chromium'), args: ['--no-sandbox'] });
try {
  const context = await browser.newContext({ viewport: { width: 1280, height: 800 } });
  const page = await context.newPage();
  const consoleErrors = [];
  page.on('pageerror', (e) => consoleErrors.push(String(e)));

  step = 'login form';
  await page.goto(url);
  await page.waitForSelector('#login:not([hidden])');
  await page.fill('#token', 'not-a-token');
  await page.click('#login-form button');
  await page.waitForFunction(() => document.querySelector('#login-error').textContent.length > 0);
  log('bad token:', await page.textContent('#login-error'));
  expect(!(await page.isHidden('#login')), 'the login form to stay after a bad token');
  await page.fill('#token', env('HDMAP_ENGINEER_TOKEN'));
  await page.click('#login-form button');
  await page.waitForSelector('#login', { state: 'hidden' });
  expect((await page.textContent('#who')).includes('(engineer)'), 'the engineer to be signed in');
  const cookies = await context.cookies();
  const session = cookies.find((c) => c.name === 'hdmap_session');
  expect(session && session.httpOnly && session.sameSite === 'Strict', 'an HttpOnly SameSite=Strict session cookie');
  expect(!page.url().includes(env('HDMAP_ENGINEER_TOKEN')), 'no token in the URL');

  step = 'regions listed and drawn';
  await page.waitForFunction((n) => document.querySelectorAll('#regions li').length === n, regions, { timeout: 10000 });
  const drawn = await page.locator('path.leaflet-interactive').count();
  log(`${regions} regions listed, ${drawn} drawn`);
  expect(drawn === regions, `${regions} region outlines on the map, got ${drawn}`);

  step = 'tile rasters';
  await page.waitForFunction(() => {
    const imgs = [...document.querySelectorAll('img.tile-raster')];
    return imgs.length > 0 && imgs.every((i) => i.complete) && imgs.some((i) => i.naturalWidth === 256);
  }, null, { timeout: 10000 });
  log(await page.locator('img.tile-raster').count(), 'tile rasters shown');

  step = 'keyboard: next region';
  await page.keyboard.press('j');
  await page.waitForSelector('#detail:not([hidden])');
  const firstId = await page.getAttribute('#regions li.selected', 'data-region');
  expect(firstId && page.url().includes('region=' + encodeURIComponent(firstId)), 'the URL to hold the selected region');
  expect((await page.textContent('#detail h3')).includes(firstId), 'the detail of the selected region');
  const latlon = await page.textContent('#detail dl');
  expect(/lat\/lon-?\d+\.\d{7}, -?\d+\.\d{7}/.test(latlon), 'lat/lon in the detail');

  step = 'the region\'s drives and evidence';
  await page.waitForFunction(() => /^\d+ cells in \d+ tiles?/.test(document.querySelector('#evidence-summary')?.textContent || ''));
  const summary = await page.textContent('#evidence-summary');
  log(summary);
  expect(!summary.startsWith('0 cells'), 'cells in the region\'s evidence');
  await page.waitForFunction((job) => [...document.querySelectorAll('.drive.supports a')].some((a) => a.textContent === job), jobId);
  await page.waitForFunction(() => {
    const imgs = [...document.querySelectorAll('#view-evidence img')];
    return imgs.length > 0 && imgs.every((i) => i.complete) && imgs.some((i) => i.naturalWidth === 256);
  });

  step = 'filter to removed regions';
  const kinds = await page.$$eval('#regions li', (lis) => lis.map((li) => li.children[1].textContent.split(' ')[0]));
  const removedCount = kinds.filter((t) => t === 'removed').length;
  expect(removedCount > 0, 'a removed region in the drive');
  await page.selectOption('#filters select[name=type]', 'CHANGE_REMOVED');
  await page.waitForFunction((n) => document.querySelectorAll('#regions li').length === n, removedCount);
  const shown = await page.$$eval('#regions li', (lis) => lis.map((li) => li.children[1].textContent.split(' ')[0]));
  expect(shown.every((t) => t === 'removed'), `only removed regions, got ${shown}`);
  expect(page.url().includes('type=CHANGE_REMOVED'), 'the URL to hold the filter');

  step = 'GeoJSON download';
  const href = await page.getAttribute('#geojson', 'href');
  const fc = await page.evaluate(async (h) => (await fetch(h)).json(), href);
  expect(fc.type === 'FeatureCollection' && fc.features.length === removedCount, `${removedCount} GeoJSON features (the filter's)`);
  expect(fc.features.every((f) => f.properties.type === 'CHANGE_REMOVED'), 'the filtered regions only');
  const [lon, lat] = fc.features[0].geometry.coordinates[0][0];
  expect(Math.abs(lat) <= 90 && Math.abs(lon) <= 180 && lat !== 0, 'WGS84 coordinates');

  step = 'open a removed region, accept it with a comment';
  const removedId = await page.getAttribute('#regions li', 'data-region');
  await page.click(`#regions li[data-region="${removedId}"]`);
  await page.waitForFunction((id) => document.querySelector('#detail h3')?.textContent.includes(id), removedId);
  const versionBefore = Number((await page.textContent('#map-version')).replace(/\D/g, ''));
  const rastersBefore = new Set(await page.$$eval('img.tile-raster', (imgs) => imgs.map((i) => i.getAttribute('src'))));
  await page.fill('#comment', comment);
  await page.click('#detail h3');  // focus leaves the text box: shortcuts work again
  await page.keyboard.press('a');
  await page.waitForFunction(() => /^(Accepted|Published)/.test(document.querySelector('#review-result')?.textContent || ''));
  log(await page.textContent('#review-result'));
  expect((await page.textContent(`#regions li[data-region="${removedId}"]`)).includes('accepted'), 'the list to show it accepted');
  expect((await page.textContent('#detail dl')).includes(comment), 'the comment in the detail');
  expect(await page.isDisabled('#accept'), 'no second review');

  step = 'the apply job publishes it: the map version and its tiles advance';
  await page.waitForFunction((v) => Number(document.querySelector('#map-version').textContent.replace(/\D/g, '')) > v,
    versionBefore, { timeout: 60000 });
  await page.waitForFunction((before) => [...document.querySelectorAll('img.tile-raster')].some((i) => !before.includes(i.getAttribute('src'))),
    [...rastersBefore], { timeout: 10000 });
  await page.waitForFunction(() => /^Published by apply job job-\S+ in map version \d+\.$/.test(document.querySelector('#review-result')?.textContent || ''));
  expect((await page.textContent('#review-result')).includes('map version ' + (await page.textContent('#map-version')).replace(/\D/g, '')),
    'the apply job\'s version is the map\'s');
  log(await page.textContent('#map-version'), '|', await page.textContent('#review-result'));
  const newVersion = (await page.textContent('#map-version')).replace(/\D/g, '');
  await page.waitForFunction((v) => document.querySelector('#caption-after')?.textContent.includes('version ' + v), newVersion);
  const before = await page.$$eval('#view-before img', (imgs) => imgs.map((i) => i.getAttribute('src')));
  const after = await page.$$eval('#view-after img', (imgs) => imgs.map((i) => i.getAttribute('src')));
  log(`before/after: ${before.length} / ${after.length} tiles,`, await page.textContent('#caption-before'));
  expect(before.length > 0 && after.length > 0, 'tiles in both views');
  expect(after.some((u) => !before.includes(u)), 'the after view to show the published tile versions');

  step = 'a shared link restores the view';
  const link = page.url();
  const page2 = await context.newPage();
  await page2.goto(link);
  await page2.waitForSelector('#detail:not([hidden])');
  expect((await page2.textContent('#detail h3')).includes(removedId), 'the linked region selected');
  expect((await page2.textContent('#detail dl')).includes('accepted'), 'its review shown as accepted');
  await page2.close();

  step = 'jobs view';
  await page.click('#tabs button[data-tab=jobs]');
  await page.waitForSelector(`#jobs li[data-job="${jobId}"]`);
  expect((await page.textContent(`#jobs li[data-job="${jobId}"]`)).includes('succeeded'), 'the drive job succeeded');
  await page.click(`#jobs li[data-job="${jobId}"]`);
  await page.waitForSelector('#job-detail:not([hidden])');
  const jobText = await page.textContent('#job-detail');
  expect(/\d+ accepted, \d+ rejected of \d+/.test(jobText), 'frames accepted/rejected in the job detail');
  const shots = process.env.HDMAP_SCREENSHOTS;
  if (shots) {
    await page.screenshot({ path: `${shots}/review-jobs.png` });
    await page.click('#tabs button[data-tab=regions]');
    await page.screenshot({ path: `${shots}/review-page.png` });
  }

  step = 'sign out, sign in as a reader';
  await page.click('#logout');
  await page.waitForSelector('#login:not([hidden])');
  await page.fill('#token', env('HDMAP_READER_TOKEN'));
  await page.click('#login-form button');
  await page.waitForSelector('#login', { state: 'hidden' });
  await page.waitForFunction((n) => document.querySelectorAll('#regions li').length === n, regions);
  await page.keyboard.press('j');
  await page.waitForSelector('#detail:not([hidden])');
  const pending = await page.$$eval('#regions li', (lis) => lis.filter((li) => li.textContent.includes('pending')).length);
  expect(await page.locator('#accept').count() === 0 && await page.locator('#reject').count() === 0, 'no review buttons for a reader');
  expect(await page.isVisible('#read-only'), 'the reader told why');
  expect(pending === regions - 1, `${regions - 1} regions still pending, got ${pending}`);
  const refused = await page.evaluate(async (id) => {
    const r = await fetch('/api/v1/ReviewChange', {
      method: 'POST', headers: { 'Content-Type': 'application/json' },
      body: JSON.stringify({ map_id: 'svc', region_id: id, decision: 'REVIEW_REJECT' }),
    });
    return [r.status, (await r.json()).code];
  }, await page.getAttribute('#regions li.selected', 'data-region'));
  expect(refused[0] === 403 && refused[1] === 'PERMISSION_DENIED', `the API to refuse a reader's review, got ${refused}`);

  step = 'an expired session';
  await context.clearCookies();
  await page.selectOption('#filters select[name=review]', 'REVIEW_PENDING');
  await page.waitForSelector('#login:not([hidden])');

  step = 'page errors';
  expect(consoleErrors.length === 0, `no script errors, got ${consoleErrors}`);
  console.log('review page: all steps passed');
} finally {
  await browser.close();
}
